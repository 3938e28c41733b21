"""The front of the az wind peak rate command over the allowed tracking excess
(problems/gbt/front.py).

Defining properties: a relaxed problem is the az b0 problem with only the tracking spec's upper
bound scaled by 10^(e/20) (and its name); a stored front point's counts are those of
qftsynth.gbt.counts on its stored design.  (That the stored designs pass their relaxed
problems is the checkers' verdict, recorded by the script: too slow for a test.)
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from qftsynth.design import load_design
from qftsynth.expr import parse_expression
from qftsynth.gbt import coupled as cp
from qftsynth.gbt.counts import CountEvaluator
from qftsynth.problem import load_problem, read_toml

ROOT = Path(__file__).resolve().parents[2]
FRONT = ROOT / "problems" / "gbt" / "front"


def _front():
    spec = importlib.util.spec_from_file_location("gbt_front", ROOT / "problems/gbt/front.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("e", [0.0, 0.3, 1.089])
def test_relaxed_problem_scales_only_the_tracking_upper_bound(e, tmp_path):
    front = _front()
    p = tmp_path / "relaxed.toml"
    p.write_text(front.relaxed_problem(e), encoding="utf-8")
    load_problem(p)  # a valid problem
    orig = read_toml(ROOT / "problems" / "gbt_az_b0.toml")
    new = read_toml(p)
    assert new["name"] == f"gbt_az_b0_track_e{front.tag(e)}"
    (i,) = [k for k, s in enumerate(orig["spec"]) if s["kind"] == "tracking"]
    w = np.logspace(-3, np.log10(5.0), 200)
    up = [parse_expression(d["spec"][i]["upper"]).frequency_response(w) for d in (orig, new)]
    np.testing.assert_allclose(np.abs(up[1]) / np.abs(up[0]), 10 ** (e / 20), rtol=1e-11)
    new["spec"][i]["upper"] = orig["spec"][i]["upper"]
    new["name"] = orig["name"]
    assert new == orig


def test_stored_front_point_counts():
    """The counts recorded for the front's last point are its stored design's."""
    front = _front()
    e = front.EXCESSES[-1]
    name = f"gbt-azel_front_e{front.tag(e)}"
    rec = json.loads((FRONT / f"{name}_params.json").read_text())
    assert rec["certificate"]["certified"]
    d = load_design(ROOT / "problems" / "mimo" / "designs" / f"{name}_az.json")
    got = CountEvaluator("az").counts(cp.eso_loop_from_design(d))
    for (sc, me), v in got.items():
        assert float(np.max(v)) == pytest.approx(rec["counts"]["az"][f"{sc}.{me}"], rel=1e-9)
