"""``Certificate.from_json`` is the inverse of ``Certificate.to_json``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from qftsynth import check_design, load_design, load_problem
from qftsynth.check import Certificate

ROOT = Path(__file__).resolve().parents[2]
# the design files that carry the certificate of the check that certified them (hand designs
# carry none)
DESIGNS = sorted(
    p
    for p in (ROOT / "problems" / "designs").glob("*.json")
    if "certificate" in json.loads(p.read_text())
)


def _bytes(obj: dict) -> str:
    return json.dumps(obj, sort_keys=True)


@pytest.mark.parametrize("path", DESIGNS, ids=lambda p: p.stem)
def test_every_bundled_certificate_round_trips_byte_for_byte(path: Path) -> None:
    data = json.loads(path.read_text())["certificate"]
    cert = Certificate.from_json(data)
    assert _bytes(cert.to_json()) == _bytes(data)
    assert cert.passed == (cert.stable and all(r.met for r in cert.specs))


def test_a_fresh_failing_certificate_round_trips() -> None:
    # the manual ex1 design violates |T| <= 1.2: a failed spec, margins-free, with notes
    problem = load_problem(ROOT / "problems" / "toolbox_ex1.toml")
    cert = check_design(
        problem,
        load_design(ROOT / "problems" / "designs" / "toolbox_ex1_manual.json"),
        plants=200,
        points=400,
    )
    back = Certificate.from_json(json.loads(json.dumps(cert.to_json())))
    assert _bytes(back.to_json()) == _bytes(cert.to_json())
    assert not back.passed
    assert [r.met for r in back.specs] == [r.met for r in cert.specs]
    assert [r.worst_excess_db for r in back.specs] == [r.worst_excess_db for r in cert.specs]


def test_an_edited_verdict_is_refused() -> None:
    data = json.loads((ROOT / "problems" / "designs" / "toolbox_ex2_synth.json").read_text())
    cert = data["certificate"]
    cert["specs"][0]["met"] = False
    with pytest.raises(ValueError, match="'met' is False"):
        Certificate.from_json(cert)


def test_a_non_number_is_refused() -> None:
    data = json.loads((ROOT / "problems" / "designs" / "toolbox_ex2_synth.json").read_text())
    data["certificate"]["specs"][0]["worst_excess_db"] = "lots"
    with pytest.raises(ValueError, match="expected a number"):
        Certificate.from_json(data["certificate"])


def test_an_edited_status_or_stability_is_refused() -> None:
    data = json.loads((ROOT / "problems" / "designs" / "toolbox_ex2_synth.json").read_text())
    cert = data["certificate"]
    with pytest.raises(ValueError, match="'status' is fail"):
        Certificate.from_json({**cert, "status": "fail"})
    with pytest.raises(ValueError, match="'status' is pass"):
        Certificate.from_json({**cert, "stable": False, "unstable_plants": 3})
    with pytest.raises(ValueError, match="unstable plants"):
        Certificate.from_json({**cert, "unstable_plants": 3})
    with pytest.raises(TypeError, match="true or false"):
        Certificate.from_json({**cert, "stable": "false"})
    specs = [dict(cert["specs"][0], worst_excess_db=True)] + cert["specs"][1:]
    with pytest.raises(TypeError, match="expected a number"):
        Certificate.from_json({**cert, "specs": specs})
