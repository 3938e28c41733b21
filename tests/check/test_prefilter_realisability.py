"""A controller-only design checked against a 2-DOF problem: tracking with F = 1 and, labelled
beside it, whether a prefilter exists (the spread condition max|T|/min|T| <= |T_U|/|T_L|).

The defining properties: the realisability excess equals the checker's own result for the
same tracking spec written in the spread form; the best margin is what the ideal prefilter
magnitude leaves on both bounds; a controller whose spread is too wide is reported as having
no prefilter; designs with a prefilter carry no such section (their certificates unchanged).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import qftsynth
from qftsynth.check import loop_response
from qftsynth.design import RationalFunction
from qftsynth.problem import problem_from_dict

ROOT = Path(__file__).resolve().parents[2]
PLANTS = 200


@pytest.fixture(scope="module")
def ex2():
    return qftsynth.load_problem(ROOT / "problems" / "toolbox_ex2.toml")


@pytest.fixture(scope="module")
def manual_c_only():
    d = qftsynth.load_design(ROOT / "problems" / "designs" / "toolbox_ex2_manual.json")
    return replace(d, prefilter=None)


def _spread_problem(ex2_toml: Path, **spec_over):
    import tomllib

    raw = tomllib.loads(ex2_toml.read_text(encoding="utf-8"))
    raw["spec"][1].update(spec_over)
    return problem_from_dict(raw)


def test_published_controller_fails_with_f1_but_a_prefilter_exists(ex2, manual_c_only):
    cert = qftsynth.check_design(ex2, manual_c_only, plants=PLANTS)
    track = next(r for r in cert.specs if r.kind == "tracking")
    assert track.worst_excess_db > 10 and track.note == "with F = 1"
    assert cert.status == "fail"  # the design as given: status is the F = 1 result
    (real,) = cert.prefilter_realisability
    assert real.name == "tracking" and real.realisable
    assert real.best_margin_db == pytest.approx(-real.spread_excess_db / 2)


@pytest.mark.parametrize("gain", [1.0, 1e-3])
def test_realisability_equals_the_spread_form_of_the_spec(ex2, manual_c_only, gain):
    design = replace(
        manual_c_only,
        controller=RationalFunction.from_arrays(
            np.array(manual_c_only.controller.num) * gain, manual_c_only.controller.den
        ),
    )
    cert = qftsynth.check_design(ex2, design, plants=PLANTS)
    (real,) = cert.prefilter_realisability
    spread = _spread_problem(ROOT / "problems" / "toolbox_ex2.toml", form="spread")
    ref = next(
        r
        for r in qftsynth.check_design(spread, design, plants=PLANTS).specs
        if r.kind == "tracking"
    )
    assert real.spread_excess_db == pytest.approx(ref.worst_excess_db, abs=1e-9)
    assert real.at_omega == pytest.approx(ref.at_omega)
    if gain == 1.0:
        assert real.realisable
    else:
        # a thousandth of the gain: the loop no longer shrinks the plant spread below the
        # tracking band, no prefilter can help and the best margin is negative
        assert not real.realisable and real.best_margin_db < -1.0


def test_best_margin_is_what_the_ideal_prefilter_magnitude_leaves(ex2, manual_c_only):
    design = replace(
        manual_c_only,
        controller=RationalFunction.from_arrays(
            np.array(manual_c_only.controller.num) * 1e-3, manual_c_only.controller.den
        ),
    )
    cert = qftsynth.check_design(ex2, design, plants=PLANTS)
    (real,) = cert.prefilter_realisability
    w = np.array([real.at_omega])
    sample = ex2.plant.resample(random=PLANTS, seed=ex2.check.seed)
    T = np.abs(loop_response(design, sample.response(w), w).tracking_no_f[:, 0])
    spec = next(s for s in ex2.specs if s.kind == "tracking")
    tu, tl = spec.upper.magnitude(w)[0], spec.lower.magnitude(w)[0]
    f_ideal = math.sqrt(tu * tl / (T.max() * T.min()))
    upper = 20 * math.log10(f_ideal * T.max() / tu)
    lower = 20 * math.log10(tl / (f_ideal * T.min()))
    assert upper == pytest.approx(lower, abs=1e-9)
    assert -upper == pytest.approx(real.best_margin_db, abs=1e-6)
    # and no other magnitude does better: both bounds move in opposite directions with |F|
    for f in (f_ideal * 0.9, f_ideal * 1.1):
        worse = max(20 * math.log10(f * T.max() / tu), 20 * math.log10(tl / (f * T.min())))
        assert worse > upper


def test_design_with_prefilter_has_no_realisability_and_its_certificate_is_unchanged(ex2):
    path = ROOT / "problems" / "designs" / "toolbox_ex2_synth.json"
    design = qftsynth.load_design(path)
    cert = qftsynth.check_design(ex2, design)
    assert cert.prefilter_realisability == ()
    assert "prefilter_realisability" not in cert.to_json()
    # the stored certificate was made with the synthesis' own check settings, so compare
    # its shape: no key added to the certificate or to any spec entry
    stored = json.loads(path.read_text(encoding="utf-8"))["certificate"]
    fresh = cert.to_json()
    assert set(fresh) == set(stored)
    assert [set(s) for s in fresh["specs"]] == [set(s) for s in stored["specs"]]


def test_one_sided_tracking_bound_is_met_by_a_gain(manual_c_only):
    import tomllib

    raw = tomllib.loads((ROOT / "problems" / "toolbox_ex2.toml").read_text(encoding="utf-8"))
    del raw["spec"][1]["lower"]
    problem = problem_from_dict(raw)
    (real,) = qftsynth.check_design(problem, manual_c_only, plants=PLANTS).prefilter_realisability
    assert real.realisable and math.isinf(real.best_margin_db)
    assert "gain" in real.note


@pytest.mark.slow
def test_cli_reports_f1_and_realisability_labelled(tmp_path, manual_c_only):
    design = tmp_path / "c_only.json"
    qftsynth.save_design(manual_c_only, design)
    problem = ROOT / "problems" / "toolbox_ex2.toml"
    cmd = [
        sys.executable,
        "-m",
        "qftsynth.cli",
        "check",
        str(problem),
        str(design),
        "--plants",
        str(PLANTS),
    ]
    # the text table and the report from one run (``--out`` writes the report and prints the
    # same text), the JSON from another
    text = subprocess.run(
        cmd + ["--out", str(tmp_path / "rep")], capture_output=True, text=True, cwd=tmp_path
    )
    assert text.returncode == 1, text.stderr
    assert "VIOLATED (with F = 1)" in text.stdout
    assert "Prefilter realisability" in text.stdout and "a prefilter exists" in text.stdout
    js = subprocess.run(cmd + ["--json"], capture_output=True, text=True, cwd=tmp_path)
    out = json.loads(js.stdout)
    assert out["prefilter_realisability"][0]["realisable"] is True
    assert next(s for s in out["specs"] if s["kind"] == "tracking")["note"] == "with F = 1"
    md = (tmp_path / "rep" / "report.md").read_text(encoding="utf-8")
    # the table header's bars are escaped, so the Markdown cell stays one cell
    assert "Prefilter realisability" in md and r"best margin dB (ideal \|F\|)" in md
