"""The telescope's MIMO compare add-on: chapter 2's RGA and the coupled-loop counts of
``qftsynth compare`` on the GBT az/el problems, equal to :mod:`qftsynth.gbt.coupled`'s."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qftsynth._plugins import MIMO_COMPARE_ADDONS, registered
from qftsynth.gbt.coupled import structure_rga, wind_rms
from qftsynth.gbt.mimo_compare import GbtMimoCompare
from qftsynth.mimo import load_mimo, load_mimo_design

ROOT = Path(__file__).resolve().parents[2]
MIMO = ROOT / "problems" / "mimo"


@pytest.fixture(scope="module")
def result():
    problem = load_mimo(MIMO / "gbt-azel.toml")
    design = load_mimo_design(MIMO / "designs" / "gbt-azel_retune_effort.json")
    addon = GbtMimoCompare(elevations=(5.0, 90.0))
    assert addon.applies(problem)
    return design, addon.run(problem, [design], ["effort"])


def test_the_addon_is_registered_for_the_mimo_compare():
    assert GbtMimoCompare in registered(MIMO_COMPARE_ADDONS)


def test_rga_and_wind_rms_are_the_coupled_models(result):
    design, res = result
    for el, (r11, r12) in zip(res.elevations, res.rga, strict=True):
        m = structure_rga(el).matrix
        assert (r11, r12) == (float(m[0, 0].real), float(m[0, 1].real))
        # the columns of an RGA sum to one (2.6)
        assert r11 + r12 == pytest.approx(1.0, abs=1e-12)
    ctrls = [ch.to_control() for ch in design.channels]
    for row in res.rows:
        np.testing.assert_allclose(row["wind_rms"], wind_rms(row["elevation"], ctrls), rtol=1e-12)
    h, rows = res.table_rows()
    assert len(rows) == 2 and len(h) == 5
    assert res.to_json()["gbt_coupled"]["designs"][0]["name"] == "effort"


def test_it_stays_out_of_other_problems():
    assert not GbtMimoCompare().applies(load_mimo(MIMO / "three-loop-pi.toml"))
