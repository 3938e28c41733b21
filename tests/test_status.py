"""Status constants: named, and equal to (and serialised as) today's strings."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import qftsynth
from qftsynth import load_design
from qftsynth.design import Design, RationalFunction
from qftsynth.status import CheckStatus, Status

ROOT = Path(__file__).resolve().parents[1]


def test_constants_are_the_strings_of_the_files() -> None:
    assert [s.value for s in Status] == [
        "feasible",
        "infeasible",
        "not_found",
        "failed",
        "unchecked",
    ]
    assert [s.value for s in CheckStatus] == ["pass", "fail"]
    assert qftsynth.FEASIBLE == "feasible" and qftsynth.PASS == "pass"
    assert json.dumps({"status": qftsynth.NOT_FOUND}) == '{"status": "not_found"}'
    assert f"{qftsynth.INFEASIBLE}".upper() == "INFEASIBLE"


def test_a_design_holds_a_constant_and_writes_the_same_bytes() -> None:
    path = ROOT / "problems" / "designs" / "toolbox_ex2_synth.json"
    design = load_design(path)
    assert design.status is Status.FEASIBLE
    raw = json.loads(path.read_text())
    assert json.dumps(design.to_json(), sort_keys=True) == json.dumps(raw, sort_keys=True)
    hand = load_design(ROOT / "problems" / "designs" / "toolbox_ex1_manual.json")
    assert hand.status is Status.UNCHECKED


def test_a_plain_string_becomes_its_constant_and_an_unknown_one_is_refused() -> None:
    c = RationalFunction((1.0,), (1.0, 1.0))
    assert Design("p", c, status="failed").status is Status.FAILED
    with pytest.raises(ValueError, match="'certified' is not a valid Status"):
        Design("p", c, status="certified")
    # a run's verdict, not a design's
    with pytest.raises(ValueError, match="not not_found"):
        Design("p", c, status=qftsynth.NOT_FOUND)


def test_a_certificate_holds_a_check_status() -> None:
    from qftsynth.check import Certificate

    data = json.loads((ROOT / "problems" / "designs" / "toolbox_ex2_synth.json").read_text())
    cert = Certificate.from_json(data["certificate"])
    assert cert.status is CheckStatus.PASS and cert.passed
    with pytest.raises(ValueError, match="'passed' is not a valid CheckStatus"):
        Certificate.from_json({**data["certificate"], "status": "passed"})
