"""Every plant form through synthesis (issue 24, item 3).

A fixed plant (an expression without parameters) used to crash synthesis before any
optimisation (``ValueError: cannot reshape array of size 0`` in ``PlantSet.member_keys``): the
plant forms had been tried through the checker but not all of them through
:func:`~qftsynth.synth.driver.run_synthesis`.  This module runs every plant form the problem
format offers against every spec kind a plain loop synthesises, with and without a prefilter
structure, so that no crash of that kind comes back unnoticed.

Every case is feasible by construction: type-1 plants ``k/(s(s+a))`` with moderate
uncertainty, a lead controller, and bounds a lead meets with room to spare.  The defining
properties are asserted: the verdict is *feasible*, the certificate that came with it passed,
and the independent checker passes the design again on a fresh plant sample (another seed).
The problems are kept small (four design frequencies, a light check) so that the whole matrix
runs in seconds.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest

from qftsynth.check import check_design
from qftsynth.cli import main
from qftsynth.design import load_design
from qftsynth.problem import Problem, problem_from_dict
from qftsynth.synth.driver import SynthesisResult, run_synthesis
from qftsynth.synth.proof import empty_bound_set, prove_infeasible

RECHECK_SEED = 12345
"""Seed of the independent re-check: not the problem's ``[check] seed`` (1, the default)."""

# two samples per interval: the four vertices (and the nominal) keep every problem small
FAMILY = {"expr": "k/(s*(s+a))", "params": {"k": [5, 20], "a": [1, 4]}, "samples": 2}
MODELS = ["10/(s*(s+1))", "5/(s*(s+2))", "20/(s*(s+4))"]
DISK_WEIGHT = "0.1*(s/50 + 1)/(s/500 + 1)"
"""10 % unmodelled dynamics rising to 100 % near 400 rad/s, well above the crossover."""
FRD_FILE = "measured.csv"

PLANTS: dict[str, dict] = {
    "fixed": {"expr": "10/(s*(s+1))"},
    "family": FAMILY,
    "models": {"models": MODELS},
    "frd": {"frd": FRD_FILE},
    "disk": {
        "expr": "10/(s*(s+1))",
        "uncertainty": {"kind": "multiplicative", "weight": DISK_WEIGHT, "points": 8},
    },
    # one interval parameter: every member's disk adds rows at every iterate
    "member_disks": {
        "expr": "k/(s*(s+2))",
        "params": {"k": [5, 20]},
        "samples": 2,
        "uncertainty": {"kind": "multiplicative", "weight": DISK_WEIGHT},
    },
    "sensor": FAMILY,
}
"""The plant forms of ``[plant]``; ``sensor`` is the family with a ``[sensor]`` added."""

SENSOR = "1/(s/300 + 1)"

# every problem has the robust-stability bound |T| <= 1.3; the kind under test is added to it.
# The effort bounds come with a requirement that needs loop gain (|S| small at low frequency,
# tracking), so that they are not met by a controller of negligible gain alone.
SENSITIVITY = {"kind": "output_disturbance", "bound": "2*s/(s + 1)", "band": [0, 10]}
TRACKING = {
    "kind": "tracking",
    "lower": "0.7/(s/0.5 + 1)",
    "upper": "1.5/(s/10 + 1)",
    "band": [0, 10],
}
"""Bounds wide enough at every frequency of the band for F = 1 (1-DOF) as well."""
SPECS: dict[str, list[dict]] = {
    "stability": [],
    "output_disturbance": [SENSITIVITY],
    "input_disturbance": [{"kind": "input_disturbance", "bound": 0.5, "band": [0, 10]}],
    "control_effort": [SENSITIVITY, {"kind": "control_effort", "bound": 3}],
    "tracking": [TRACKING],
    # |F·C·S|: control effort with F = 1 (1-DOF); with a prefilter structure the prefilter
    # stage runs for the effort alone, as a ceiling on |F|
    "reference_effort": [SENSITIVITY, {"kind": "reference_effort", "bound": 3}],
}

CONTROLLER = {
    "structure": "k*(s/z + 1)/(s/p + 1)",
    "params": {"k": [0.01, 1e4], "z": [0.01, 1e3], "p": [0.1, 1e4]},
}
PREFILTER = {"structure": "1/(s/wf + 1)", "params": {"wf": [0.1, 100]}}


def _write_frd(path: Path) -> None:
    """Measured responses of the three models of :data:`MODELS`.

    The data extend two decades below and three above the checked range (0.01..1000 rad/s):
    synthesis samples the loop up to 100 times above the check range, and a frequency outside
    the measured band is an input error, not an extrapolation.
    """
    w = np.logspace(-3, 6, 450)
    s = 1j * w
    responses = [10 / (s * (s + 1)), 5 / (s * (s + 2)), 20 / (s * (s + 4))]
    header = "omega," + ",".join(f"P{i}_re,P{i}_im" for i in range(len(responses)))
    rows = [
        f"{w[k]:.17g}," + ",".join(f"{r[k].real:.17g},{r[k].imag:.17g}" for r in responses)
        for k in range(w.size)
    ]
    path.write_text("\n".join(["# three measured plants, rad/s", header, *rows]) + "\n")


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Directory holding the measured data the ``frd`` problems refer to."""
    d = tmp_path_factory.mktemp("plant_forms")
    _write_frd(d / FRD_FILE)
    return d


def problem_data(form: str, kind: str, dof: int) -> dict:
    """The problem (as parsed TOML) of plant ``form``, spec ``kind``, 1-DOF or 2-DOF."""
    d = {
        "format": "qftsynth-problem/1",
        "name": f"{form}-{kind}-{dof}dof",
        "plant": copy.deepcopy(PLANTS[form]),
        "frequencies": {
            "design": [0.1, 1, 10, 100],
            "check": {"min": 0.01, "max": 1000, "points": 300},
        },
        "spec": [{"kind": "stability", "bound": 1.3}] + copy.deepcopy(SPECS[kind]),
        "check": {"plants": 50},
        "controller": copy.deepcopy(CONTROLLER),
        "solver": {"time_limit": 30, "starts": 1},
    }
    if form == "sensor":
        d["sensor"] = {"expr": SENSOR}
    if dof == 2:
        d["prefilter"] = copy.deepcopy(PREFILTER)
    return d


def assert_certified(problem: Problem, result: SynthesisResult) -> None:
    """The defining properties of a *feasible* verdict."""
    design = result.design
    assert design.status == "feasible"
    assert result.certificate.passed
    assert design.certificate is not None and design.certificate["status"] == "pass"
    # the verdict does not rest on the synthesis' own check: a fresh plant sample agrees
    again = check_design(problem, design, seed=RECHECK_SEED)
    assert again.passed, [(s.name, s.worst_excess_db) for s in again.specs if not s.met]


SLOW = {
    ("disk", "tracking", 2),
    ("member_disks", "tracking", 2),
    ("fixed", "tracking", 2),
    ("frd", "input_disturbance", 1),
    ("frd", "input_disturbance", 2),
    ("frd", "output_disturbance", 1),
    ("frd", "output_disturbance", 2),
    ("frd", "reference_effort", 2),
}
"""Cases of more than about two seconds.  Tracking with a free prefilter on these forms runs
the joint polish of C and F; the measured plants give the synthesis no closed-loop poles to
keep stable, so its exchange meets (and the checker rejects) unstable loops for a while."""

LOOP_ONLY = ("stability", "output_disturbance", "input_disturbance", "control_effort")
"""Kinds that leave the prefilter unused: their 2-DOF design is the 1-DOF one (same C, no F),
so the 2-DOF variant runs on two forms only, to keep the module within its time."""

CASES = [
    pytest.param(
        form,
        kind,
        dof,
        id=f"{form}-{kind}-{dof}dof",
        marks=[pytest.mark.slow] if (form, kind, dof) in SLOW else [],
    )
    for form in PLANTS
    for kind in SPECS
    for dof in (1, 2)
    if not (dof == 2 and kind in LOOP_ONLY and form not in ("fixed", "family"))
]
PROOF_CASES = [
    pytest.param(form, kind, dof, id=f"{form}-{kind}-{dof}dof")
    for form in PLANTS
    for kind in SPECS
    for dof in (1, 2)
]


@pytest.mark.parametrize("form,kind,dof", CASES)
def test_every_plant_form_synthesises(form: str, kind: str, dof: int, base: Path) -> None:
    problem = problem_from_dict(problem_data(form, kind, dof), base=base)
    # the convex backend alone: the NLP polish of ``auto`` would triple the run time and is
    # not where a plant form enters (the command-line cases below run ``auto``)
    result = run_synthesis(problem, backend="convex", seed=0)
    assert_certified(problem, result)
    if dof == 2 and kind in ("tracking", "reference_effort"):
        # the prefilter stage ran: the design carries the F it fitted
        assert result.design.prefilter is not None


# -- no proof of infeasibility for a feasible problem ----------------------------------------


@pytest.mark.parametrize("form,kind,dof", PROOF_CASES)
def test_feasible_problem_gets_no_infeasibility_proof(
    form: str, kind: str, dof: int, base: Path
) -> None:
    # synthesis asks for a structure-free proof when its first attempt fails; on a problem
    # that has a certified design any proof is a false one (and the search must not crash
    # building its rows: per-member bounds, a sensor, |F·C·S| with a free prefilter)
    problem = problem_from_dict(problem_data(form, kind, dof), base=base)
    assert prove_infeasible(problem) is None


def test_a_repeated_plant_does_not_make_a_bound_set_empty() -> None:
    # every member of a fixed plant, and the nominal repeated as a vertex, gives the same
    # circle twice; round-off on the twin must not count as excluding the whole circle
    c0, r = 0.3 + 0.1j, 0.7
    alpha, beta, gamma = (
        np.ones(2),
        np.full(2, -np.conj(c0)),
        np.full(2, abs(c0) ** 2 - r * r),
    )  # |c - c0| <= r, twice
    assert not empty_bound_set(alpha, beta, gamma)


def test_proof_sees_the_sensor_in_the_loop() -> None:
    # with H = 100 the reference reaches the output as P·C/(1 + 100·P·C) ≈ 1/100, so
    # |S| <= 0.5 and |P·C·S| <= 0.1 hold together; without H they cannot (S + T = 1)
    data = {
        "format": "qftsynth-problem/1",
        "name": "sensor-gain",
        "plant": {"expr": "10/(s*(s+1))"},
        "sensor": {"expr": "100"},
        "frequencies": {"design": [0.1, 1, 10, 100]},
        "spec": [
            {"kind": "output_disturbance", "bound": 0.5, "band": [0, 1]},
            {"kind": "tracking", "lower": "0.001", "upper": "0.1", "band": [0, 1]},
        ],
        "check": {"plants": 10},
        "controller": CONTROLLER,
    }
    problem = problem_from_dict(data)
    assert prove_infeasible(problem) is None
    result = run_synthesis(problem, backend="convex", seed=0)
    assert_certified(problem, result)


# -- the command line ------------------------------------------------------------------------


def _toml_value(v: object) -> str:
    """One value in TOML (inline tables and arrays), enough for the problems here."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string of printable ASCII is a TOML basic string
    if isinstance(v, (int, float)):
        return "inf" if v == math.inf else repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {type(v).__name__}")


def write_problem(data: dict, path: Path) -> Path:
    """``data`` as a problem file, every table inline."""
    path.write_text("".join(f"{k} = {_toml_value(v)}\n" for k, v in data.items()))
    return path


def _synth_cli(path: Path, out: Path, capsys: pytest.CaptureFixture) -> dict:
    """``qftsynth synth PATH --out OUT --json``: exit 0 and its summary."""
    rc = main(["synth", str(path), "--out", str(out), "--json", "--seed", "0"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0, summary
    assert summary["status"] == "feasible"
    return summary


def _refuse_constant(name: str):
    raise AssertionError(f"design.json holds {name}, which is not JSON")


def _assert_written_design_certified(path: Path, out: Path) -> None:
    from qftsynth.problem import load_problem

    # strict JSON (RFC 8259): no Infinity or NaN, which other languages' parsers refuse
    json.loads((out / "design.json").read_text(), parse_constant=_refuse_constant)
    design = load_design(out / "design.json")
    assert design.status == "feasible" and design.certificate["status"] == "pass"
    assert check_design(load_problem(path), design, seed=RECHECK_SEED).passed


def test_cli_fixed_plant_with_two_t_bounds(tmp_path: Path, capsys) -> None:
    # the reported case: a fixed plant, robust stability and a sensor-noise |T| bound
    data = {
        "format": "qftsynth-problem/1",
        "name": "fixed-plant",
        "plant": {"expr": "10/(s*(s+1))"},
        "frequencies": {"design": [0.1, 1, 10, 100], "check": {"points": 300}},
        "spec": [
            {"kind": "stability", "bound": 1.3, "name": "|T| <= 1.3"},
            {
                "kind": "stability",
                "bound": 0.2,
                "band": [100, math.inf],
                "name": "noise |T| <= 0.2 above 100 rad/s",
            },
        ],
        "check": {"plants": 50},
        "controller": CONTROLLER,
        "solver": {"time_limit": 30},
    }
    path = write_problem(data, tmp_path / "fixed.toml")
    _synth_cli(path, tmp_path / "out", capsys)
    _assert_written_design_certified(path, tmp_path / "out")


@pytest.mark.parametrize(
    "form,kind,dof",
    [("frd", "tracking", 1), ("sensor", "tracking", 2), ("member_disks", "output_disturbance", 2)],
)
def test_cli_plant_forms(form: str, kind: str, dof: int, tmp_path: Path, capsys) -> None:
    # through the file: the measured data are found relative to the problem file
    _write_frd(tmp_path / FRD_FILE)
    path = write_problem(problem_data(form, kind, dof), tmp_path / "problem.toml")
    _synth_cli(path, tmp_path / "out", capsys)
    _assert_written_design_certified(path, tmp_path / "out")
